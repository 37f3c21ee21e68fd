#pragma once

#include "CoreMinimal.h"
#include "AnimGraphNode_Base.h"
#include "AnimNode_RsmtPose.h"
#include "AnimGraphNode_RsmtPose.generated.h"

/// The editor side of FAnimNode_RsmtPose: "rsmt Pose" in the Anim Blueprint's context menu.
UCLASS()
class RSMTEDITOR_API UAnimGraphNode_RsmtPose : public UAnimGraphNode_Base
{
	GENERATED_BODY()

public:
	UPROPERTY(EditAnywhere, Category = "Settings")
	FAnimNode_RsmtPose Node;

	virtual FText GetNodeTitle(ENodeTitleType::Type TitleType) const override;
	virtual FText GetTooltipText() const override;
	virtual FString GetNodeCategory() const override;
};
