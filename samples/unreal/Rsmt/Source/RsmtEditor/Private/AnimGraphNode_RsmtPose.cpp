#include "AnimGraphNode_RsmtPose.h"

#include "Internationalization/Text.h"
#include "Modules/ModuleManager.h"

#define LOCTEXT_NAMESPACE "RsmtEditor"

FText UAnimGraphNode_RsmtPose::GetNodeTitle(ENodeTitleType::Type TitleType) const
{
	return LOCTEXT("Title", "rsmt Pose");
}

FText UAnimGraphNode_RsmtPose::GetTooltipText() const
{
	return LOCTEXT("Tooltip", "The pose of the actor's Rsmt Character component (stylized transitions on this skeleton).");
}

FString UAnimGraphNode_RsmtPose::GetNodeCategory() const
{
	return TEXT("rsmt");
}

#undef LOCTEXT_NAMESPACE

IMPLEMENT_MODULE(FDefaultModuleImpl, RsmtEditor)
