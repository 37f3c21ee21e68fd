#pragma once

#include "CoreMinimal.h"
#include "Subsystems/WorldSubsystem.h"
#include "RsmtRigMath.h"
#include "RsmtSubsystem.generated.h"

class URsmtCharacterComponent;

/// Owns the rsmt model for a game world and steps every URsmtCharacterComponent once per model
/// frame in one rsmt_step_batch call (rsmt::ue::CharacterSet).
UCLASS()
class RSMT_API URsmtSubsystem : public UTickableWorldSubsystem
{
	GENERATED_BODY()

public:
	virtual void Initialize(FSubsystemCollectionBase& Collection) override;
	virtual void Deinitialize() override;
	virtual bool DoesSupportWorldType(const EWorldType::Type WorldType) const override;
	virtual void Tick(float DeltaTime) override;
	virtual TStatId GetStatId() const override;

	/// The loaded model (null when loading failed; the log says why).
	const rsmt::Model* GetModel() const { return Model.id() ? &Model : nullptr; }
	const rsmt::ue::CharacterSet& GetCharacters() const { return Characters; }
	/// Fraction of the way between the last two model frames.
	float GetAlpha() const { return Clock ? Clock->alpha() : 1.0f; }

	void Join(URsmtCharacterComponent* Component, const rsmt::Character& Character);
	void Leave(URsmtCharacterComponent* Component, rsmt_character Character);

private:
	rsmt::Model Model;
	TUniquePtr<rsmt::ue::StepClock> Clock;
	rsmt::ue::CharacterSet Characters;
	UPROPERTY()
	TArray<TObjectPtr<URsmtCharacterComponent>> Members;
};
